#include "AnimNode_RsmtPose.h"

#include "Animation/AnimInstance.h"
#include "Animation/AnimInstanceProxy.h"
#include "BoneContainer.h"
#include "BonePose.h"
#include "GameFramework/Actor.h"

void FAnimNode_RsmtPose::PreUpdate(const UAnimInstance* InAnimInstance)
{
	const AActor* Owner = InAnimInstance ? InAnimInstance->GetOwningActor() : nullptr;
	const URsmtCharacterComponent* C = Owner ? Owner->FindComponentByClass<URsmtCharacterComponent>() : nullptr;
	if (C)
	{
		C->Snapshot(Snap);
	}
	else
	{
		Snap.bValid = false;
	}
}

void FAnimNode_RsmtPose::Evaluate_AnyThread(FPoseContext& Output)
{
	Output.ResetToRefPose();
	if (!Snap.bValid)
	{
		return;
	}
	const FBoneContainer& Bones = Output.Pose.GetBoneContainer();
	const float* P = Snap.Pose.data();
	const FQuat MeshInv = Snap.MeshRelative.GetRotation().Inverse();
	for (int32 K = 0; K < Snap.Parents.Num(); K++)
	{
		if (!Snap.Driven[K] && K != Snap.Hips)
		{
			continue; // keeps its rest pose
		}
		const FCompactPoseBoneIndex Index = Bones.MakeCompactPoseIndex(FMeshPoseBoneIndex(K));
		if (Index.GetInt() == INDEX_NONE)
		{
			continue; // not in this LOD
		}
		const float* Q = P + 10 + 4 * K;
		FQuat Rot(Q[0], Q[1], Q[2], Q[3]);
		// A bone without a parent: rsmt gives it relative to the actor, the pose wants the component.
		if (Snap.Parents[K] < 0)
		{
			Rot = MeshInv * Rot;
		}
		FTransform& T = Output.Pose[Index];
		T.SetRotation(Rot.GetNormalized());
		if (K == Snap.Hips)
		{
			FVector H(P[7], P[8], P[9]);
			if (Snap.Parents[K] < 0)
			{
				H = Snap.MeshRelative.InverseTransformPosition(H);
			}
			T.SetTranslation(H);
		}
	}
}
